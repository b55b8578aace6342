//! Many clients do not lock out everyone else: a follower takes only a pose slot (not a belief
//! subscriber, whose service admits 8), the pose service admits 128 by default (`[clients]`
//! keys), and control and status have room of their own. 64 `fuzzyloc pose --follow` processes
//! plus `status`, `relocalize` and `belief` against the real daemon. Watchdogs only, no timing
//! assertions.

use std::time::Instant;

use fuzzyloc_core::map::builtin;
use fuzzyloc_core::Pose2;
use fuzzyloc_e2e::client_support::{run_cli, Followers};
use fuzzyloc_e2e::synth::{Rates, Script, SynthPublisher};
use fuzzyloc_e2e::{daemon_config, unique_root, wait_for, Proc, Scratch, WATCHDOG};

const FOLLOWERS: usize = 64;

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
    // A follower started before any daemon serves the root fails at once (exit 1, by design:
    // "no daemon"); the followers come after the daemon answers, as an operator starts them.
    // (This wait was missing: the test passed only while the followers' first use of the CLI
    // built it, which took longer than the daemon's start-up.)
    wait_for("fuzzylocd to answer `fuzzyloc status`", || {
        if let Some(st) = daemon.try_status() {
            panic!("fuzzylocd exited ({st}): {}", daemon.stderr_text());
        }
        run_cli(Some(&root), &["status"])
            .status
            .success()
            .then_some(())
    });

    let mut followers = Followers::spawn(&root, FOLLOWERS, 60);
    // Every follower prints a pose (watchdog).
    followers.wait_all_printed(Instant::now() + WATCHDOG, || {
        daemon
            .try_status()
            .map(|st| format!("fuzzylocd exited ({st}): {}", daemon.stderr_text()))
    });
    assert!(
        followers.errors.is_empty(),
        "followers complained: {:?}",
        followers.errors
    );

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
    followers.assert_running();
}
