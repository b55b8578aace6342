//! fuzzylocd as a real process on real iceoryx2 services: configuration errors, the
//! single-daemon-per-root lock, recovery after `kill -9`, clean signal handling.
//! Every wait is a watchdog; nothing asserts on timing.

use std::process::Command;

use fuzzyloc_core::map::builtin;
use fuzzyloc_core::Pose2;
use fuzzyloc_e2e::synth::{Rates, Script, SynthPublisher};
use fuzzyloc_e2e::{daemon_config, fuzzylocd, unique_root, Observer, Proc, Scratch, WATCHDOG};
use fuzzyloc_shm::{ControlKind, ControlRequest};

#[test]
fn a_malformed_config_exits_2_and_names_the_key() {
    let dir = Scratch::new();
    let root = unique_root("badcfg");
    let typo = format!(
        "{}\n[extractor]\nbreak_distanse_m = 1.0\n",
        daemon_config(&root, "")
    );
    let bad_value = daemon_config(&root, "budget_ms = \"fast\"");
    for (text, key) in [
        (typo, "extractor.break_distanse_m"),
        (bad_value, "budget_ms"),
    ] {
        let path = dir.write("bad.toml", &text);
        let mut p = Proc::daemon(&path);
        let status = p
            .wait_timeout(WATCHDOG)
            .expect("a bad config must end the daemon");
        assert_eq!(status.code(), Some(2), "stderr: {}", p.stderr_text());
        assert!(
            p.stderr_text().contains(&format!("`{key}`")),
            "stderr: {}",
            p.stderr_text()
        );
    }
    // Usage errors are code 2 too.
    let out = Command::new(fuzzylocd())
        .arg("--no-such-flag")
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let out = Command::new(fuzzylocd())
        .args(["--config", "/nonexistent/x.toml"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent/x.toml"));
}

#[test]
fn print_config_is_a_valid_config() {
    let out = Command::new(fuzzylocd())
        .arg("--print-config")
        .output()
        .unwrap();
    assert!(out.status.success());
    let dir = Scratch::new();
    let path = dir.write("defaults.toml", &String::from_utf8(out.stdout).unwrap());
    let out = Command::new(fuzzylocd())
        .arg("--config")
        .arg(&path)
        .arg("--check")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Waits until the daemon on `root` answers a status request (it is up and owns the root).
fn wait_serving(obs: &mut Observer, d: &mut Proc) {
    let r = obs.request_until_served(ControlRequest::new(ControlKind::GetStatus, 0));
    assert!(d.try_status().is_none(), "daemon died: {}", d.stderr_text());
    let r = r.unwrap_or_else(|| panic!("no status reply; stderr: {}", d.stderr_text()));
    assert!(r.is_accepted());
}

#[test]
fn a_second_daemon_on_the_same_root_refuses() {
    let dir = Scratch::new();
    let root = unique_root("twice");
    let cfg = dir.write("d.toml", &daemon_config(&root, ""));
    let mut first = Proc::daemon(&cfg);
    let mut obs = Observer::new(&root);
    wait_serving(&mut obs, &mut first);

    let mut second = Proc::daemon(&cfg);
    let status = second
        .wait_timeout(WATCHDOG)
        .expect("the second daemon must exit");
    assert_eq!(status.code(), Some(1), "stderr: {}", second.stderr_text());
    let msg = second.stderr_text();
    assert!(
        msg.contains("already serves root") && msg.contains(&root),
        "stderr: {msg}"
    );
    assert!(
        msg.contains(&format!("pid {}", first.pid())),
        "names the live daemon: {msg}"
    );

    // The first one is unaffected and still answers.
    wait_serving(&mut obs, &mut first);
    first.signal(libc::SIGTERM);
    let st = first
        .wait_timeout(WATCHDOG)
        .expect("SIGTERM must stop the daemon");
    assert_eq!(
        st.code(),
        Some(0),
        "clean exit on SIGTERM: {}",
        first.stderr_text()
    );
}

#[test]
fn after_kill_9_a_new_daemon_starts_and_serves() {
    let dir = Scratch::new();
    let root = unique_root("kill9");
    let cfg = dir.write("d.toml", &daemon_config(&root, ""));
    let mut obs = Observer::new(&root);
    let mut first = Proc::daemon(&cfg);
    wait_serving(&mut obs, &mut first);
    first.kill9();

    let mut second = Proc::daemon(&cfg);
    wait_serving(&mut obs, &mut second);
    // It also serves the data path: scans in, poses out.
    let map = builtin("office").unwrap();
    let feeder = SynthPublisher::spawn(
        &root,
        map,
        Script::still(Pose2::new(2.0, 4.85, 0.3)),
        Rates::default(),
    );
    let pose = obs.next_pose_where(WATCHDOG, |p| p.scan_seq > 0);
    assert!(
        pose.is_some(),
        "no pose from the restarted daemon: {}",
        second.stderr_text()
    );
    feeder.stop().expect("publisher");
    second.signal(libc::SIGINT);
    let st = second
        .wait_timeout(WATCHDOG)
        .expect("SIGINT must stop the daemon");
    assert_eq!(st.code(), Some(0), "{}", second.stderr_text());
}

#[test]
fn force_clean_removes_the_daemon_services_then_serves() {
    let dir = Scratch::new();
    let root = unique_root("force");
    let cfg = dir.write("d.toml", &daemon_config(&root, ""));
    {
        let mut obs = Observer::new(&root);
        let mut first = Proc::daemon(&cfg);
        wait_serving(&mut obs, &mut first);
        // Refused while a daemon serves the root.
        let out = Command::new(fuzzylocd())
            .args(["--force-clean", "--config"])
            .arg(&cfg)
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(1));
        assert!(String::from_utf8_lossy(&out.stderr).contains("already serves root"));
        first.kill9();
    }
    let mut cmd = Command::new(fuzzylocd());
    cmd.args(["--force-clean", "--config"])
        .arg(&cfg)
        .env("FUZZYLOC_LOG", "info");
    let mut second = Proc::spawn("fuzzylocd", cmd);
    // Nobody may hold the services while they are force-removed: open them only once the
    // daemon says it serves.
    fuzzyloc_e2e::wait_for("the daemon to serve", || {
        assert!(
            second.try_status().is_none(),
            "died: {}",
            second.stderr_text()
        );
        second.stderr_text().contains("serving root").then_some(())
    });
    let mut obs = Observer::new(&root);
    wait_serving(&mut obs, &mut second);
    assert!(
        second.stderr_text().contains("--force-clean"),
        "{}",
        second.stderr_text()
    );
    second.signal(libc::SIGTERM);
    assert_eq!(
        second.wait_timeout(WATCHDOG).and_then(|s| s.code()),
        Some(0)
    );
}
