//! fuzzylocd's start-up on a large map, as a real process: while it builds the grid it answers
//! `fuzzyloc status` with "building the grid, n %" and publishes that state with its progress;
//! then it serves and writes the grid cache, and the next start takes the grid from the cache.
//! A damaged cache is rebuilt, and a stop during the build is clean. States are asserted, never
//! times: the build of the 100 m floor's grid on one thread with a 12 m laser range takes seconds
//! on any machine (2.5 s on the project's), a status answer milliseconds.

use std::path::Path;

use fuzzyloc_e2e::client_support::{fuzzyloc_bin, run_cli};
use fuzzyloc_e2e::{fuzzylocd, unique_root, wait_for, Observer, Proc, Scratch, WATCHDOG};
use fuzzyloc_shm::{DaemonStatus, DAEMON_STATE_BUILDING, DAEMON_STATE_WAITING};

/// A square floor of `n × n` rooms of 10 m, each wall piece with a 1 m door (as the grid
/// benchmark's floor), as map TOML.
fn floor_map_toml(n: usize) -> String {
    let side = 10.0 * n as f64;
    let mut walls = vec![
        [0.0, 0.0, side, 0.0],
        [side, 0.0, side, side],
        [side, side, 0.0, side],
        [0.0, side, 0.0, 0.0],
    ];
    for k in 1..n {
        let c = k as f64 * 10.0;
        for s in 0..n {
            let a = s as f64 * 10.0;
            let d = 2.0 + ((k * 7 + s * 3) % 6) as f64;
            walls.push([c, a, c, a + d]);
            walls.push([c, a + d + 1.0, c, a + 10.0]);
            walls.push([a, c, a + d, c]);
            walls.push([a + d + 1.0, c, a + 10.0, c]);
        }
    }
    let lines: Vec<String> = walls.iter().map(|w| format!("  {w:?},")).collect();
    format!(
        "name = \"floor{side}\"\nwalls = [\n{}\n]\n",
        lines.join("\n")
    )
}

fn config(root: &str, map: &Path, cache_dir: &Path) -> String {
    format!(
        "root = {root:?}\nmap = {:?}\ncache_dir = {:?}\n[laser_mount]\nx_m = 0.0\ny_m = 0.0\n\
         heading_deg = 0.0\n[grid]\nthreads = 1\nmax_range_m = 12.0\n",
        map.display().to_string(),
        cache_dir.display().to_string()
    )
}

/// The next status sample (watchdog), failing with the daemon's log if it died.
fn next_status(obs: &Observer, d: &mut Proc) -> DaemonStatus {
    let s = obs.next_status(WATCHDOG);
    assert!(d.try_status().is_none(), "daemon died: {}", d.stderr_text());
    s.unwrap_or_else(|| panic!("no status sample; log:\n{}", d.stderr_text()))
}

/// Reads status samples until the daemon serves; checks that the build's progress never went
/// back meanwhile. Returns the first sample that is not "building".
fn until_serving(obs: &Observer, d: &mut Proc) -> DaemonStatus {
    let mut last_pm = 0;
    loop {
        let s = next_status(obs, d);
        match s.building_permille() {
            Some(pm) => {
                assert!(pm >= last_pm, "progress went back: {last_pm} -> {pm}");
                last_pm = pm;
            }
            None => return s,
        }
    }
}

#[test]
fn a_daemon_building_a_large_grid_says_so_and_then_starts_from_its_cache() {
    let dir = Scratch::new();
    let root = unique_root("startup");
    let map = dir.write("floor.toml", &floor_map_toml(10));
    let cache = dir.path().join("cache");
    let cfg = dir.write("d.toml", &config(&root, &map, &cache));
    let cache_file = cache.join(format!("grid-{root}.bin"));

    // Both binaries built first: a build would outlast the grid's.
    let _ = (fuzzylocd(), fuzzyloc_bin());
    // Cold: subscribed before the daemon starts, so its first status sample is seen.
    let obs = Observer::new(&root);
    let mut d = Proc::daemon(&cfg);
    let first = next_status(&obs, &mut d);
    assert_eq!(first.state_code(), DAEMON_STATE_BUILDING, "{first:?}");
    assert!(!first.is_localized() && first.scans_seen == 0);

    let o = run_cli(Some(&root), &["status"]);
    let text = String::from_utf8_lossy(&o.stdout).to_string();
    assert_eq!(
        o.status.code(),
        Some(0),
        "{text}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(
        text.starts_with("state       building the grid, ") && text.contains(" %"),
        "{text}"
    );
    let o = run_cli(Some(&root), &["status", "--json"]);
    let js: serde_json::Value = serde_json::from_slice(&o.stdout).expect("status --json");
    assert_eq!(js["state"], "building the grid", "{js}");
    let pct = js["build_percent"].as_f64().expect("build_percent");
    assert!((0.0..=100.0).contains(&pct), "{js}");
    // What needs the belief waits for it, with a reason that says why.
    let o = run_cli(Some(&root), &["relocalize"]);
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("building the grid"), "{err}");

    let serving = until_serving(&obs, &mut d);
    assert_eq!(serving.state_code(), DAEMON_STATE_WAITING, "{serving:?}");
    assert!(
        serving.seq > first.seq,
        "one status sequence across the build"
    );
    let log = wait_for("the cache to be written", || {
        let log = d.stderr_text();
        assert!(!log.contains("cannot write the grid cache"), "{log}");
        log.contains("grid cache written").then_some(log)
    });
    assert!(log.contains("no grid cache at"), "{log}");
    assert!(log.contains("grid built in"), "{log}");
    assert!(log.contains("serving root"), "{log}");
    assert!(cache_file.is_file());
    d.signal(libc::SIGTERM);
    assert_eq!(d.wait_timeout(WATCHDOG).and_then(|s| s.code()), Some(0));

    // Warm: the grid comes from the cache. (A new subscriber: the old one still holds the first
    // daemon's later samples.)
    let obs = Observer::new(&root);
    let mut d = Proc::daemon(&cfg);
    let serving = until_serving(&obs, &mut d);
    assert_eq!(serving.state_code(), DAEMON_STATE_WAITING, "{serving:?}");
    let log = d.stderr_text();
    assert!(log.contains("grid from the cache"), "{log}");
    assert!(!log.contains("grid built in"), "{log}");
    d.signal(libc::SIGTERM);
    assert_eq!(d.wait_timeout(WATCHDOG).and_then(|s| s.code()), Some(0));

    // Damaged: the cache is refused with its reason and the grid built again; a stop during
    // that build ends the daemon cleanly.
    let mut bytes = std::fs::read(&cache_file).unwrap();
    let n = bytes.len();
    bytes[n / 2] ^= 0x40;
    std::fs::write(&cache_file, &bytes).unwrap();
    let obs = Observer::new(&root);
    let mut d = Proc::daemon(&cfg);
    wait_for("the cache to be refused", || {
        assert!(d.try_status().is_none(), "daemon died: {}", d.stderr_text());
        d.stderr_text().contains("building again").then_some(())
    });
    let building = next_status(&obs, &mut d);
    assert_eq!(building.state_code(), DAEMON_STATE_BUILDING, "{building:?}");
    assert!(d.stderr_text().contains("corrupt"), "{}", d.stderr_text());
    d.signal(libc::SIGTERM);
    let st = d.wait_timeout(WATCHDOG);
    assert_eq!(
        st.and_then(|s| s.code()),
        Some(0),
        "{st:?}: {}",
        d.stderr_text()
    );
    assert!(
        d.stderr_text().contains("stopped while building the grid"),
        "{}",
        d.stderr_text()
    );
}

#[test]
fn a_cache_directory_other_users_may_write_to_is_refused_with_exit_code_2() {
    use std::os::unix::fs::PermissionsExt;
    let dir = Scratch::new();
    let root = unique_root("cachedir");
    let open = dir.path().join("open");
    std::fs::create_dir(&open).unwrap();
    std::fs::set_permissions(&open, std::fs::Permissions::from_mode(0o777)).unwrap();
    let text = format!(
        "root = {root:?}\nmap = \"office\"\ncache_dir = {:?}\n[laser_mount]\nx_m = 0.0\n\
         y_m = 0.0\nheading_deg = 0.0\n",
        open.display().to_string()
    );
    let cfg = dir.write("d.toml", &text);
    let mut d = Proc::daemon(&cfg);
    let st = d.wait_timeout(WATCHDOG).expect("refused at once");
    assert_eq!(st.code(), Some(2), "{}", d.stderr_text());
    let log = d.stderr_text();
    assert!(
        log.contains("cache_dir") && log.contains("other users may write to it"),
        "{log}"
    );
    assert!(log.contains(&open.display().to_string()), "{log}");
}
