//! Many clients do not lock out everyone else: a follower takes only a pose slot (not a belief
//! subscriber, whose service admits 8), the pose service admits 128 by default (`[clients]`
//! keys), and control and status have room of their own. 64 `fuzzyloc pose --follow` processes
//! plus `status`, `relocalize` and `belief` against the real daemon. Watchdogs only, no timing
//! assertions.

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use fuzzyloc_core::map::builtin;
use fuzzyloc_core::Pose2;
use fuzzyloc_e2e::client_support::{fuzzyloc_bin, run_cli};
use fuzzyloc_e2e::synth::{Rates, Script, SynthPublisher};
use fuzzyloc_e2e::{daemon_config, unique_root, Proc, Scratch, WATCHDOG};

const FOLLOWERS: usize = 64;

/// Kills the followers that are still running when the test ends (also on failure).
struct Followers(Vec<Child>);

impl Drop for Followers {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

#[test]
fn followers_64_plus_status_relocalize_and_belief() {
    let dir = Scratch::new();
    let root = unique_root("cap64");
    let cfg = dir.write("d.toml", &daemon_config(&root, ""));
    let map = builtin("office").expect("office");
    let _robot = SynthPublisher::spawn(
        &root,
        map,
        Script::still(Pose2::new(3.0, 4.85, 0.0)),
        Rates::default(),
    );
    let mut daemon = Proc::daemon(&cfg);

    let (tx, rx) = mpsc::channel::<(usize, String)>();
    let mut followers = Followers(Vec::new());
    for i in 0..FOLLOWERS {
        let mut child = Command::new(fuzzyloc_bin())
            .env_remove("FUZZYLOC_ROOT")
            .args(["--root", &root, "--timeout", "60", "pose", "--follow"])
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn follower");
        let out = child.stdout.take().unwrap();
        let err = child.stderr.take().unwrap();
        let tx_out = tx.clone();
        std::thread::spawn(move || {
            let mut lines = BufReader::new(out).lines().map_while(Result::ok);
            if let Some(line) = lines.next() {
                let _ = tx_out.send((i, line));
            }
            // Keep reading: a closed pipe would end the follower (broken pipe, exit 0).
            for _ in lines {}
        });
        let tx_err = tx.clone();
        std::thread::spawn(move || {
            for l in BufReader::new(err).lines().map_while(Result::ok) {
                let _ = tx_err.send((i, format!("stderr: {l}")));
            }
        });
        followers.0.push(child);
    }
    drop(tx);
    // Every follower prints a pose (watchdog).
    let mut seen = [false; FOLLOWERS];
    let mut errors = Vec::new();
    let end = Instant::now() + WATCHDOG;
    while seen.iter().any(|s| !s) {
        assert!(
            Instant::now() < end,
            "watchdog: {} of {FOLLOWERS} followers printed a pose; errors {errors:?}; daemon:\n{}",
            seen.iter().filter(|s| **s).count(),
            daemon.stderr_text()
        );
        assert!(
            daemon.try_status().is_none(),
            "fuzzylocd exited: {}",
            daemon.stderr_text()
        );
        if let Ok((i, line)) = rx.recv_timeout(Duration::from_millis(200)) {
            if let Some(e) = line.strip_prefix("stderr: ") {
                errors.push(format!("{i}: {e}"));
            } else {
                assert!(line.starts_with("seq "), "follower {i}: {line}");
                seen[i] = true;
            }
        }
    }
    assert!(errors.is_empty(), "followers complained: {errors:?}");

    // With 64 followers up, the operator still gets status, relocalize and a belief picture.
    // A generous request timeout: 64 followers keep the two cores busy.
    let o = run_cli(Some(&root), &["--timeout", "30", "status"]);
    assert_eq!(
        o.status.code(),
        Some(0),
        "status: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let o = run_cli(Some(&root), &["--timeout", "30", "relocalize"]);
    assert_eq!(
        o.status.code(),
        Some(0),
        "relocalize: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(String::from_utf8_lossy(&o.stdout).contains("relocalizing"));
    let png = dir.path().join("b.png");
    let o = run_cli(
        Some(&root),
        &["--timeout", "30", "belief", "--png", png.to_str().unwrap()],
    );
    assert_eq!(
        o.status.code(),
        Some(0),
        "belief: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(png.exists());

    // No follower died meanwhile.
    for (i, c) in followers.0.iter_mut().enumerate() {
        assert!(c.try_wait().unwrap().is_none(), "follower {i} exited");
    }
}
